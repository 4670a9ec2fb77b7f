"""Datasets the lab makes: scripted demonstrations recorded as LeRobotDatasets (`scripted`)."""
