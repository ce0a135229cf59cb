"""leakgym_agents: the command line, the quickstart pipeline, and the training of detectors and speed policies."""
