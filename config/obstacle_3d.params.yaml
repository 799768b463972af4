# ROS 2 parameters to fly obstacle_3d with `ros2 run`, one file for every node
# (the scenario is found through the ament index: build with colcon first):
#   ros2 run team_control ellipsoid_planner   --ros-args --params-file obstacle_3d.params.yaml
#   ros2 run team_control uav_controller      --ros-args --params-file obstacle_3d.params.yaml -r __ns:=/uav1
#   ros2 run team_control kinematic_simulator --ros-args --params-file obstacle_3d.params.yaml
#   ros2 run team_control flight_recorder     --ros-args --params-file obstacle_3d.params.yaml -p output:=bag_obstacle_3d
# (one uav_controller per member; the member defaults to the namespace).
/**:
  ros__parameters:
    scenario: package://team_control/config/obstacle_3d.yaml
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
