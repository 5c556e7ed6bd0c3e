"""
Thin rclpy adapters: the five nodes of the graph and the launcher.

Nodes convert messages to numbers, call the pure core (model, signals, evaluation, bag) and
publish. Topic names and QoS come from :mod:`kaplan_fcr_ros.topics`.
"""
