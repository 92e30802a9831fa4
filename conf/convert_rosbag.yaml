# distill data convert-rosbag: ROS1 .bag / ROS2 bag (sqlite3, mcap) -> frame store
# (distill/data/convert/rosbag.py)
# distill data convert-rosbag bag=<bag> out=<store dir> topics.rgb=/camera/color/image_raw \
#     topics.depth=/camera/depth_registered/image_raw topics.camera_info=/camera/color/camera_info
bag: ???                # ROS2 bag folder, ROS1 .bag file, or a list of split ROS1 .bag files
out: ???                # the frame store folder to write
overwrite: false
name: null              # dataset name; null: the sequence name
sequence: null          # sequence name; null: the bag's file / folder name
split: train            # the split (in dataset.yaml) that the sequence belongs to
topics:
  rgb: ???              # sensor_msgs/Image (rgb8 bgr8 rgba8 bgra8 mono8) or CompressedImage
  depth: ???            # Image 16UC1 (mm, x depth_scale) or 32FC1 (m); registered to rgb
  confidence: null      # optional Image 8UC1/16UC1/32FC1, e.g. the ToF IR amplitude
  camera_info: null     # CameraInfo of the rgb camera (k, width, height); or set intrinsics
  scan: null            # optional sensor_msgs/LaserScan
  odom: null            # nav_msgs/Odometry for the pose (or use tf_chain)
  tf: /tf               # tf2_msgs/TFMessage topics read when tf_chain is set
  tf_static: /tf_static
tf_chain: null          # e.g. [map, odom, base_link]: pose = composed transforms, frame last
max_skew_ms:            # nearest-stamp match to the rgb stamp must be within these
  depth: 20
  confidence: 20
  scan: 50
  pose: 50
stamp: header           # header (message header stamp) | bag (bag receive time)
every_n: 1              # keep every n-th synchronised frame
max_frames: null        # stop after this many frames
resize_to: null         # null: rgb and depth sizes must agree; rgb | depth | [H, W]: resample
                        #   (rgb area/bilinear, depth/conf exact nearest, one pixel-centre
                        #   convention: distill/data/resize.py; intrinsics scaled, no reprojection)
depth_scale: 0.001      # metres per unit of 16UC1 depth (> 0)
confidence_range: null  # [low, high] raw values mapped to 0..1 (clipped); null: full dtype
                        #   range (8-bit 0..255, 16-bit 0..65535, float 0..1)
intrinsics: null        # {fx: .., fy: .., cx: .., cy: ..} of the rgb image; wins over camera_info
T_base_camera: null     # 4x4 camera optical frame in the robot base; null: identity (noted)
T_base_lidar: null      # 4x4 LiDAR frame in the robot base; null: identity (noted)
require_pose: true      # false: frames without a pose within skew are kept with empty pose
typestore: ros2_humble  # message definitions for bags that carry none (rosbags Stores name)
rgb_ext: .png           # .png (lossless) or .jpg
on_error: raise         # raise | skip (frames with undecodable images dropped and counted)
