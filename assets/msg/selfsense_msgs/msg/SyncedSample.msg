# One synchronised sample: an image message paired with the joint-state
# message nearest in time. Messages are named by topic and by the MCAP
# sequence number on that topic's channel.
# header.stamp is the image's capture stamp.
std_msgs/Header header
string image_topic
uint32 image_sequence
uint64 image_log_time
string joint_topic
uint32 joint_sequence
uint64 joint_log_time
# joint-state stamp minus image stamp, nanoseconds
int64 skew_nanos
