"""
The Kaplan unit model: servos, turbine characteristic, waterway and FCR governor.

Pure numpy. Every block steps arrays of shape ``(n,)``: ``n`` independent lanes (units, tests
or parameter sets), so one implementation serves a ROS node (``n = 1``), an in-process run
and a batched sweep. Nothing here imports rclpy.
"""
