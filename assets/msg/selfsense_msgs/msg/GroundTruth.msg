# What the simulator knows about one rendered frame: how much of each robot
# part is visible, and whether the robot sees itself.
# header.stamp is the frame's capture stamp.
std_msgs/Header header
string image_topic
uint32 image_sequence
# robot parts, e.g. left_arm, left_gripper, right_arm, right_gripper
string[] part
# visible pixels of each part
uint32[] visible_pixels
# visible pixels of each part divided by the image's pixel count
float64[] visible_fraction
# true when the robot's arms are in view
bool is_self
