"""reactor_control: the controller side (PID, NPID, TDOF-NPID, PSO and relay tuning)."""
