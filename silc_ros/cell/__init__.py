"""The cell's job protocol and its durable state, as plain Python (no rclpy, no clock of its own)."""
