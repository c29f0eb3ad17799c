"""The paper's robust multi-UAV MEC system: parameters, channel, tasks, computing, rewards, environments."""
