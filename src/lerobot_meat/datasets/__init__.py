"""Datasets the lab makes: scripted demonstrations (`scripted`), conversions from other formats (`convert`),
and the one way both write a LeRobotDataset (`writing`)."""
