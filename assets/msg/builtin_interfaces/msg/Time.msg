# Time since the Unix epoch, split into seconds and nanoseconds.
int32 sec
uint32 nanosec
