"""dmg_planner: the online Dexterous Manipulation Graph (ROS-free core) and its planner node."""
