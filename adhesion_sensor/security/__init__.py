"""SROS2 for the package's nodes: the least-privilege policy, the keystore, the enclaves
(``cryptography`` only; no ROS import)."""
