# How sitcost reads a Navigation2 robot's ROS 2 bags (rosbag2 folders or bare .mcap files).
# These are the defaults; a dataset overrides any key in <data>/rosbag.yaml (e.g. its world).
topics:
  particle_cloud: /particle_cloud   # nav2_msgs/msg/ParticleCloud: the belief (binned into states)
  amcl_pose: /amcl_pose             # geometry_msgs/msg/PoseWithCovarianceStamped: where no cloud
  odom: /odom                       # nav_msgs/msg/Odometry: the actions between AMCL updates
  cmd_vel: /cmd_vel                 # geometry_msgs/msg/Twist or TwistStamped: the nominal speed
  tf: /tf                           # tf2_msgs/msg/TFMessage: odom -> base where /odom is absent
  goal: /goal_pose                  # geometry_msgs/msg/PoseStamped: the goal of each leg
  # action goals, by service introspection (the navigator's own goals: used before /goal_pose)
  navigate_to_pose: /navigate_to_pose/_action/send_goal/_service_event  # NavigateToPose
  route_goal: /compute_and_track_route/_action/send_goal/_service_event  # ComputeAndTrackRoute
                                    # or ComputeRoute (/compute_route/...): node ids or poses
  truth: /sitcost/truth             # simulated bags only: the true pose, for evaluation
frames:
  map: map
  odom: odom
  base: [base_link, base_footprint]
world: null               # the site's world (datasets/worlds/<name>.yaml or a path); its
                          # `timezone` (IANA) turns the bags' UTC into local situation features
nominal_speed_m_s: null   # the controller's max speed; default: median commanded speed moving
max_gap_s: 30.0           # odometry silent longer than this = a clock jump
actions: soft             # odometry -> actions: soft (a forward at every moving step that
                          # advances a cell with the step's share of a metre: the evidence
                          # places the boundary) or cells (a forward per cell crossed by dead
                          # reckoning; its phase drifts with odometry error)
evidence: belief          # Viterbi evidence: belief (log b_k), hard, tempered or flat
