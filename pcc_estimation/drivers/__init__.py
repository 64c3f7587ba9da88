"""Hardware drivers: the IMU stream (pyserial) and its frame protocol."""
