"""Mission entry script, rosbag2 recorder, bag analysis and the paper's figures."""
