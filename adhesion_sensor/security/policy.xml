<?xml version="1.0" encoding="UTF-8"?>
<!--
  Least-privilege SROS2 policy of adhesion_sensor (policy format 0.2.0, as `ros2 security`
  reads it). Each enclave is granted exactly the topics and services its node uses, in the
  node's fullest configuration: the observer under use_sim_time, plain or managed (lifecycle);
  the plant with /clock, a GNSS route and torque commands; the recorder of all four
  recordable topics under use_sim_time. Names are those of the shipped
  launch file (nodes in the root namespace). Every node also needs /rosout, /parameter_events,
  its own ~/ parameter services and ~/get_type_description.
  Roles for people and tools: monitor (reads estimates and diagnostics, no parameters) and
  operator (the monitor's rights plus the observer's parameter and lifecycle services).
  Written into a keystore by `adhesion-keystore create DIR`; checked against running nodes by
  test/test_security_policy.py. No comment may stand inside <enclaves> (sros2 0.13 fails on it).
-->
<policy version="0.2.0">
  <enclaves>
    <enclave path="/adhesion/observer">
      <profiles>
        <profile ns="/" node="adhesion_observer">
          <topics publish="ALLOW">
            <topic>adhesion/estimate</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
            <topic>~/transition_event</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>joint_states</topic>
            <topic>gnss/fix</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
            <service>~/change_state</service>
            <service>~/get_state</service>
            <service>~/get_available_states</service>
            <service>~/get_available_transitions</service>
            <service>~/get_transition_graph</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/adhesion/plant">
      <profiles>
        <profile ns="/" node="adhesion_plant">
          <topics publish="ALLOW">
            <topic>joint_states</topic>
            <topic>plant/truth</topic>
            <topic>gnss/fix</topic>
            <topic>/clock</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>plant/torque_command</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/adhesion/controller">
      <profiles>
        <profile ns="/" node="traction_controller">
          <topics publish="ALLOW">
            <topic>plant/torque_command</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>adhesion/estimate</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/adhesion/recorder">
      <profiles>
        <profile ns="/" node="adhesion_recorder">
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>joint_states</topic>
            <topic>plant/truth</topic>
            <topic>adhesion/estimate</topic>
            <topic>gnss/fix</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/adhesion/monitor">
      <profiles>
        <profile ns="/" node="adhesion_monitor">
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>adhesion/estimate</topic>
            <topic>/diagnostics</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/adhesion/operator">
      <profiles>
        <profile ns="/" node="adhesion_operator">
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>adhesion/estimate</topic>
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/adhesion_observer/transition_event</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
          <services request="ALLOW">
            <service>/adhesion_observer/describe_parameters</service>
            <service>/adhesion_observer/get_parameter_types</service>
            <service>/adhesion_observer/get_parameters</service>
            <service>/adhesion_observer/list_parameters</service>
            <service>/adhesion_observer/set_parameters</service>
            <service>/adhesion_observer/set_parameters_atomically</service>
            <service>/adhesion_observer/change_state</service>
            <service>/adhesion_observer/get_state</service>
            <service>/adhesion_observer/get_available_states</service>
            <service>/adhesion_observer/get_available_transitions</service>
            <service>/adhesion_observer/get_transition_graph</service>
          </services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
