# One planner decision at a 20 Hz tick (paper, "Querying Future Sensor Space for Control").
std_msgs/Header header
# candidate translation headings in the body frame, radians (11, ascending)
float32[] headings
# corridor clearance per heading and forecast step, metres (headings x steps, row-major)
float32[] clearance
# eq. safe-speed bound per heading (lower quartile over the horizon), m/s
float32[] speed_bound
# utility per heading (higher is better)
float32[] utility
# predicted proximity per heading (clearance <= 0.58 m in >= 2 of the first 3 steps)
bool[] proximity
# current footprint proximity in the selected corridor
bool current_proximity
# index of the chosen heading
int32 chosen
bool braking
bool realigning
# the command issued, after limits (body frame)
float32 vx
float32 vy
float32 wz
