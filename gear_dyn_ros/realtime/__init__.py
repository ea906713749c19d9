"""ROS-free real-time simulation and command schedules (a sample source)."""
