# A compressed image; format names the codec, e.g. "jpeg" or "png".
std_msgs/Header header
string format
uint8[] data
