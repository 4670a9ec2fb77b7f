"""Datasets the lab makes: scripted demonstrations (`scripted`), conversions from other layouts (`convert`),
and the one way both write a LeRobotDataset (`writing`)."""
