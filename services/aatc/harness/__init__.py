"""Test harnesses above the client library, the bench and the nodes: the bench's
link over Zenoh (``lockstep``: simulated drones flying through ``aatc.client``)
and the cluster's fault drills (``drill``)."""
