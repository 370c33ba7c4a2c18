"""Zenoh processes: the router (``router``), the service node wrapping the
``Area`` core (``service``), the single-process dev node (``devnode``); their
Zenoh configuration is ``aatc.config``.  Nodes only adapt the pure core."""
