//! What is simulated: ship deck motion, vehicle with autopilot inner loop, IMU, camera, contact,
//! scenarios and the lockstep runner.
