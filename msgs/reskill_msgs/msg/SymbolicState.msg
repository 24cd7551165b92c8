# What the precondition monitor judges of one belief (/reskill/symbolic_state), with the
# model's preconditions: one per nominal skill (where it may start), then the goal.
std_msgs/Header header          # the belief's
string[] names                  # the preconditions, in the model's order (the goal last)
float64[] probability           # rho(s) = P(precondition holds | state), per name
bool[] holds                    # probability >= 0.5
int32 applicable_skill          # the nominal skill to run (highest that holds); -1: none
bool goal                       # the goal's precondition holds
bool failure                    # no skill's precondition holds and the goal's does not
float64[18] state               # the belief state judged
string model_sha256             # the model that judged it
