# A skill starting or ending on the robot (/reskill/skill_events), as the skill executor runs
# it. The end of a nominal or a recovery skill is a robot action; a task's start begins a new
# episode (the state estimator's protocol mode counts both).
string KIND_TASK="task"
string KIND_NOMINAL="nominal"
string KIND_RECOVERY="recovery"
std_msgs/Header header
string kind                     # task, nominal or recovery
string skill                    # the nominal skill's name, the recovery's, or the task's strategy
bool start                      # true when it starts, false when it ends
int32 failure_mode              # recovery: the failure mode it recovers from; else -1
int32 target                    # recovery: the precondition it aims at; else -1
string outcome                  # at the end: what came of it (empty at the start)
