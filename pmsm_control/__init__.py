"""pmsm_control: BNTSMC+FTDO speed control of PMSM drives for ROS 2 Jazzy.

The core (``model``, ``control``, ``experiments``, ``logs``) imports neither rclpy
nor python-can; ``drive_can`` holds the CAN protocol and ``nodes`` the thin ROS 2
adapters.
"""
