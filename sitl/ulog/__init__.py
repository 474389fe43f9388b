"""Flight logs in PX4's ULog format: the writer and the topics (PX4's names, fields and units)."""
