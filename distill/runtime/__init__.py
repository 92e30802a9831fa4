"""The onboard fusion runtime: validity, scale calibration, fusion, back-projection and the
local costmap. Imports numpy and OpenCV only (ONNX Runtime, torch, TensorRT, rclpy and
rosbags behind optional imports), so it runs on the robot without the training stack."""
