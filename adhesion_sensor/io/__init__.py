"""io layer of adhesion_sensor (README "Architecture")."""
