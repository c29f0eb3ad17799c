"""B worlds x M UAVs flown one slot at a time behind one backend protocol: the paper's ideal kinematics, the whole
ruckig -> MAVLink -> vehicle chain in this process, or that chain in worker processes."""
