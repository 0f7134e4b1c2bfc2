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
# which field was planned on: forecast, persistence_far (nothing observed within the 5 m gate)
# or persistence_invalid (the learned forecast failed the check against the auxiliary filter)
string field_source
# mean |window minimum| difference between the learned forecast and the auxiliary filter, metres
# (NaN where no check ran: persistence, kalman, oracle, or beyond the gate)
float32 disagreement
# per heading: the chosen speed along it meets a forecast obstacle within the horizon
bool[] conflict
# held risk level and whether the risk speed profile is on (hysteresis)
float32 risk_level
bool slow_profile
