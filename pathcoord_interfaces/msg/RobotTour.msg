# One robot's share of a fleet tour (pathcoord_interfaces/action/ComputeFleetTour).
string robot                      # the robot's name (robot_names of the goal, or robot0, robot1, ...)
int32[] order                     # the goals this robot visits, in order: indices into the goal's goals
nav_msgs/Path path                # the robot's tour: from its start through its goals (and back, if return_to_start)
float64 length                    # length of the path
