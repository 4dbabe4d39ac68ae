rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 1675156158
  starting_time:
    nanoseconds_since_epoch: 1797150176091412534
  message_count: 219
  topics_with_message_count:
  - topic_metadata:
      name: /diagnostics
      type: diagnostic_msgs/msg/DiagnosticArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 2147483647
          nsec: 4294967295
        lifespan:
          sec: 2147483647
          nsec: 4294967295
        liveliness: automatic
        liveliness_lease_duration:
          sec: 2147483647
          nsec: 4294967295
        avoid_ros_namespace_conventions: false
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 2147483647
          nsec: 4294967295
        lifespan:
          sec: 2147483647
          nsec: 4294967295
        liveliness: automatic
        liveliness_lease_duration:
          sec: 2147483647
          nsec: 4294967295
        avoid_ros_namespace_conventions: false
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 2147483647
          nsec: 4294967295
        lifespan:
          sec: 2147483647
          nsec: 4294967295
        liveliness: automatic
        liveliness_lease_duration:
          sec: 2147483647
          nsec: 4294967295
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
    message_count: 115
  - topic_metadata:
      name: /job_command
      type: std_msgs/msg/String
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 2147483647
          nsec: 4294967295
        lifespan:
          sec: 2147483647
          nsec: 4294967295
        liveliness: automatic
        liveliness_lease_duration:
          sec: 2147483647
          nsec: 4294967295
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
    message_count: 27
  - topic_metadata:
      name: /pulse_width_map
      type: std_msgs/msg/Float32MultiArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 2147483647
          nsec: 4294967295
        lifespan:
          sec: 2147483647
          nsec: 4294967295
        liveliness: automatic
        liveliness_lease_duration:
          sec: 2147483647
          nsec: 4294967295
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_0599f6f85b4bfca379873a0b4375a0aca022156bd2d7021275d116ed1fa8bfe0
    message_count: 25
  - topic_metadata:
      name: /topography_image
      type: sensor_msgs/msg/Image
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 2147483647
          nsec: 4294967295
        lifespan:
          sec: 2147483647
          nsec: 4294967295
        liveliness: automatic
        liveliness_lease_duration:
          sec: 2147483647
          nsec: 4294967295
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47
    message_count: 26
  - topic_metadata:
      name: /topography_scan
      type: std_msgs/msg/Float32MultiArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 2147483647
          nsec: 4294967295
        lifespan:
          sec: 2147483647
          nsec: 4294967295
        liveliness: automatic
        liveliness_lease_duration:
          sec: 2147483647
          nsec: 4294967295
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_0599f6f85b4bfca379873a0b4375a0aca022156bd2d7021275d116ed1fa8bfe0
    message_count: 26
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - test4_seed0_0.mcap
  files:
  - path: test4_seed0_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797150176091412534
    duration:
      nanoseconds: 1675156158
    message_count: 219
  custom_data: null
  ros_distro: jazzy
