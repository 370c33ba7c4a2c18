"""Zenoh processes: the router (``router``), the service node wrapping the
``Area`` core (``service``), the single-process dev node (``devnode``) and
their configuration (``config``).  Nodes only adapt the pure core."""
