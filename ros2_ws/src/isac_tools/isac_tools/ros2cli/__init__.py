"""ros2cli-like verbs (``isac topic|service|node|param|bag``) over rclpy's graph API and
rosbags, for an install without ros2cli. Output follows ros2cli; see docs/CLI.md,
"ros2cli verbs", for where it differs."""
