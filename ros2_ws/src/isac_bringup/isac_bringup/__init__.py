"""Mission entry script and its config, the rosbag2 recorder and the scene visualizer."""
