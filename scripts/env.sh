# Sourced by the README's commands: DDS on loopback and a private domain unless already set.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
if [ -z "${ROS_DOMAIN_ID:-}" ]; then
  export ROS_DOMAIN_ID="$((1 + $$ % 100))"
  export ADHESION_AUTO_DOMAIN=1   # the test harness may move each test to its own domain
fi
