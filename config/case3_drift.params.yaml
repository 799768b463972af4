# ROS 2 parameters to fly case3_drift with `ros2 run`, one file for every node
# (the scenario is found through the ament index: build with colcon first):
#   ros2 run team_control ellipsoid_planner   --ros-args --params-file case3_drift.params.yaml
#   ros2 run team_control uav_controller      --ros-args --params-file case3_drift.params.yaml -r __ns:=/uav1
#   ros2 run team_control kinematic_simulator --ros-args --params-file case3_drift.params.yaml
#   ros2 run team_control flight_recorder     --ros-args --params-file case3_drift.params.yaml -p output:=bag_case3_drift
# (one uav_controller per member; the member defaults to the namespace).
/**:
  ros__parameters:
    scenario: package://team_control/config/case3_drift.yaml
/kinematic_simulator:
  ros__parameters:
    mode: lockstep
/**/uav_controller:
  ros__parameters:
    lockstep: true
    pose_source: team
/flight_recorder:
  ros__parameters:
    mode: lockstep
