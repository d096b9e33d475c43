rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 3799000000
  files:
  - duration:
      nanoseconds: 3799000000
    message_count: 7600
    path: bag.db3
    starting_time:
      nanoseconds_since_epoch: 1000000
  message_count: 7600
  relative_file_paths:
  - bag.db3
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1000000
  storage_identifier: sqlite3
  topics_with_message_count:
  - message_count: 3800
    topic_metadata:
      name: /joint_states
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 3800
    topic_metadata:
      name: /plant/truth
      offered_qos_profiles: ''
      serialization_format: cdr
      type: adhesion_msgs/msg/PlantState
      type_description_hash: 
        RIHS01_b7d1e9c8daadb7c15b62830d53b17456b490c26c455488dc9402e9b6e227c6f6
  version: 8
