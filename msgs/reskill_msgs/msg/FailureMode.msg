# The failure mode of a state judged a failure (/reskill/failure_mode).
std_msgs/Header header          # the judged belief's
int32 mode                      # the most probable failure mode (component of the model's GMM)
float64[] posterior             # p(mode | state) for every mode, summing to 1
float64[18] state               # the state classified
string model_sha256             # the model that classified it
