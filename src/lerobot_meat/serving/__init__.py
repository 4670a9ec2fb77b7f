"""Serving MEAT to a robot from another process: `lerobot-meat-policy-server` (LeRobot 0.4)."""
