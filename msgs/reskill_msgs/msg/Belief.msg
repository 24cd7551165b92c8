# The state estimator's belief over the 18-D world state (/reskill/belief): the most likely
# state in the order of names (the layout of WorldState: base frame, m, rad) and its spread.
std_msgs/Header header
string[18] names
float64[18] state
float64[18] variance          # per dimension (m^2, rad^2); 0: measured directly
float64[9] handle_covariance  # row-major 3x3 covariance of handle_x, handle_y, handle_z (m^2)
uint32 observations           # handle observations the estimate rests on (since its last reset)
uint32 actions                # robot actions (skill ends) counted since the task started
builtin_interfaces/Time task_start  # the stamp of that task's start event (zero before any):
                                    # a belief of another task's counts is never taken for it
