"""
The rig a flight is flown and recorded on, without ROS: the simulator's and the recorder's cores.

ros/simulator_node.py and ros/recorder_node.py feed them what they receive and publish or
write what they answer; the rules are tested here on a fake clock (test/rig/).
"""
