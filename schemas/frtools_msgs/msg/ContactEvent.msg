# A contact that matters for evaluation: obstacle contact (collision) or base contact (fall).
std_msgs/Header header
# obstacle or base
string kind
# the robot body and the other geom's body
string robot_body
string other_body
# normal force in newtons (positive)
float32 force
