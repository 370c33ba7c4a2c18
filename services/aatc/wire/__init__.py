"""The AATC wire protocol: key expressions (``keys``), message schemas
(``messages``) and sequence-number checks (``seq``).  ``docs/protocol.md``
documents all of it for implementers in other languages."""
