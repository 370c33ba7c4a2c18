"""The drone service core (pure): an ``Area`` ingests telemetry and emits commands."""
