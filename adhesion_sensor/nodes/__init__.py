"""nodes layer of adhesion_sensor (README "Architecture")."""
