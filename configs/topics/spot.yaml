# Boston Dynamics Spot (spot_ros driver) -> `depth-wm convert rosbag BAG --topics spot`.
# The front-left fisheye camera is grey (mono8, replicated to 3 channels); `depth_in_visual` is the
# front-left depth registered to that camera (16UC1 millimetres, 0 = invalid), so pixels line up.
rgb_topic: /spot/camera/frontleft/image
depth_topic: /spot/depth/frontleft/depth_in_visual
odom_topic: /spot/odometry
camera_info_topic: /spot/camera/frontleft/camera_info
# cmd_topic: /spot/cmd_vel   (uncomment if the bag recorded velocity commands; needed for --action-from commands)
