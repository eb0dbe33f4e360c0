name: yaw
