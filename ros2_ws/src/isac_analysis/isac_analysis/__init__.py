"""Analysis of recorded missions: bag I/O, metrics, verdict, figures, animation, comparison (no rclpy)."""
