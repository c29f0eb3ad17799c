"""The ground station: setpoints out over each UAV's link, telemetry in, position fixes into the Kalman filter."""
