# Ground truth of the simulated world, for evaluation only (a real robot has no such topic).
# state holds the 18 dimensions reskill learns over, in the order of names (base frame, m, rad):
# q1..q7, gripper, tcp_x, tcp_y, tcp_z, handle_x, handle_y, handle_z, handle_angle,
# hinge_angle, door_yaw, tcp_roll.
std_msgs/Header header
string[18] names
float64[18] state
uint64 seed        # seed and index of the episode, as given to /reskill/sim/reset
uint64 episode
string handle
bool door_open     # the hinge is at or past the task's success angle
