"""The test bench: simulated drones and manned aircraft, checks, report, event log."""
