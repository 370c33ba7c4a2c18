"""AATC: autonomous air traffic control for drones.

The package is layered: pure algorithms (``geo``, ``scenario``, ``planning``,
``reactive``, ``service``, ``bench``) know nothing of I/O or Zenoh; ``cli`` and
``nodes`` adapt them to the outside world.  ``docs/architecture.md`` maps it.
"""

__version__ = "0.1.0"
