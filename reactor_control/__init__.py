"""reactor_control: the controller side: the laws (PID, NPID, TDOF-NPID, cascade, NMPC), the closed loops, tuning."""
