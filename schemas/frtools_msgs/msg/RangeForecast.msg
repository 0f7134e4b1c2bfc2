# The forecast the planner used at one 20 Hz tick (docs/format.md, section 4.4).
std_msgs/Header header
# persistence, kalman, futureray or oracle (oracle is privileged: diagnostics only)
string forecaster
# K forecast steps, DT seconds apart, of J bearings over [-45, 45] deg
uint32 steps
uint32 bearings
float32 dt
# steps x bearings, row-major, step 1 first; metres, in (0, 6]
float32[] ranges
# encounter risk in [0, 1]
float32 risk
# false when the planner fell back to persistence (minimum observed range >= 5 m)
bool used
