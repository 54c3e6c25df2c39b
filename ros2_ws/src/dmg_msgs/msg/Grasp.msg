# A parallel-gripper grasp G = <g1, g2, Q>, expressed in the object frame
# (the gripper frame at the initial grasp, the paper's Sigma_g).

# Fingertip contact point g1 of finger 1 [m, object frame].
geometry_msgs/Point finger1
# Fingertip contact point g2 of finger 2 [m, object frame].
geometry_msgs/Point finger2
# Gripper orientation Q [unit quaternion (x, y, z, w), object frame]: its y axis is the grasp
# line from finger 1 to finger 2, its z axis the approach direction (palm towards fingertips).
geometry_msgs/Quaternion orientation
