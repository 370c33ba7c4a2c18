"""AATC: autonomous air traffic control for drones.

The package is layered (``aatc.layers`` lists the floors; ``docs/architecture.md``
draws them): the algorithms (``geo``, ``reactive``, ``scenario``, ``planning``,
``service``, ``bench``) take and return plain data and never touch Zenoh, though a few
of their modules read or write files (scenario and airspace files, the patch store, a
run's report); ``client``, ``security``, ``nodes`` and ``loadgen`` adapt them to Zenoh;
``aatc.commands`` is the command line.  Every import points down the floors.
"""

__version__ = "0.1.0"
