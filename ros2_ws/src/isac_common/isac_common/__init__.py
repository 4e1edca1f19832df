"""isac_common: the mission contract shared by every isac-ros2 package.

Modules: :mod:`scenario` (Scenario, loader, shipped scenario files), :mod:`vehicle` (Table II
parameters), :mod:`simtime` (plan time <-> sim time), :mod:`topics` (topic/service names, types and
QoS kinds), :mod:`qos` (rclpy QoS profiles of those kinds), :mod:`units` (dBm <-> W, dB),
:mod:`accel` (the optional-numba switch), :mod:`node_runtime` (every node's main loop).
"""
