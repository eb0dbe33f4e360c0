# The four actions concatenated: one random segment of each, in the order yaw, roll, pitch, shake.
name: all
