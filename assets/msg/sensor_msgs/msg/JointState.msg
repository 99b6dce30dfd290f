# State of a set of joints: names with position (rad), velocity (rad/s) and effort (N m).
std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
