# One REPS query of recovery training (/reskill/training_progress, TrainRecoveries feedback).
std_msgs/Header header
uint32 query                    # index of the query, from 0
int32 failure_mode              # the recovery trained: from failure mode i ...
int32 target                    # ... to precondition j (the goal last)
float64 q_before                # its success probability before the query
float64 q_after                 # and after
float64 vof                     # the skill graph's value of failures after the query
uint32 budget_used              # queries spent, of
uint32 budget
