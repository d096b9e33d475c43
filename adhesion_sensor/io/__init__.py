"""io layer of adhesion_sensor (docs/architecture.md)."""
