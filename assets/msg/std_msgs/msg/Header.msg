# Timestamp and coordinate frame of the data in a message.
builtin_interfaces/Time stamp
string frame_id
