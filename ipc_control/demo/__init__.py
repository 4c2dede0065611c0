"""The headless demo: the node processes, the scripted scenario and its checks."""
