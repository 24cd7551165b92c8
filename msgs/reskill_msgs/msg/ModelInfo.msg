# A model file (/reskill/model announces the current one; latched).
string path                     # absolute path of the file
string sha256                   # hex digest of its bytes
string profile                  # the training profile it was trained with
float64 vof                     # its skill graph's value of failures
uint32 failure_modes            # number of failure modes
bool loaded                     # the file was read and checked (false: path and reason only)
