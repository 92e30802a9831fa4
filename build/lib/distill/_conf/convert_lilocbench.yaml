# distill data convert-lilocbench: a LILocBench sequence folder -> frame store
# (distill/data/convert/lilocbench.py)
# distill data convert-lilocbench root=<dynamics_0> out=<store dir> poses=<gt_poses.txt>
root: ???              # sequence folder holding camera_*/{color,depth}/images/<sec>.<nsec>.png
out: ???               # the frame store folder to write
overwrite: false
name: null             # dataset name; null: the sequence folder's name
cameras: null          # camera folders to convert (each becomes a sequence); null: all camera_*
                       #   (they must share intrinsics: a frame store holds one camera)
split: test            # the split (in dataset.yaml) the camera sequences belong to
intrinsics: null       # intrinsics yaml, may contain {camera}, relative to root; null: search
                       #   <camera>/intrinsics.yaml, <camera>/color/intrinsics.yaml, ...
poses: null            # TUM ground truth (timestamp tx ty tz qx qy qz qw), relative to root
                       #   or the working folder; null: no poses
require_pose: true     # false: frames without a pose within skew are kept with empty pose
max_skew_ms:           # nearest-stamp match to the colour stamp must be within these
  depth: 20
  pose: 50
depth_scale: 0.001     # metres per depth PNG unit (RealSense default: 1 mm)
resize_to: null        # null: colour and depth sizes must agree; rgb | depth | [H, W]
T_base_camera: null    # 4x4 camera optical frame in the robot base; null: identity (noted)
every_n: 1             # keep every n-th synchronised frame (per camera)
max_frames: null       # at most this many frames per camera
rgb_ext: .png          # .png (lossless) or .jpg
on_error: raise        # raise | skip (unreadable images dropped and counted)
