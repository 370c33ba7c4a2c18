"""The real-time load generator: thousands of simulated drones against a live service.

``aatc bench load`` (or ``python -m loadtest`` from the repository root) flies N
drones on city missions at 1 Hz, each report spread evenly over the second,
through the client library's bulk path (``aatc.client.fleet``), against a
dev node it starts in a separate process or, with ``--connect``, any service
reachable through the routers given.  It measures latency, misses, losses of
separation, the CPU and memory of every process and the service's own
compute; see ``docs/loadtest.md``.

Modules: ``missions`` (where the drones fly: pluggable sources), ``sim``
(vectorised drone physics and the separation check), ``ledger`` (matching
commands to reports; latency and miss accounting), ``procstat`` (/proc),
``engine`` (the real-time loop), ``report`` (table, JSON, plot),
``devserve`` (the dev node process), ``commands`` (the CLI).  All but
``engine``, ``devserve`` and ``commands`` are pure.
"""
