"""The robot: its parameters (`model.robot`), its file (`model.robot_file`, TOML presets and user files),
the straight-cable kinematics (`model.kinematics`), the universal-joint pulleys (acc. Sec. 2.1,
`model.pulley`) and the desired trajectories (dyn. Sec. 4: helix, trapezoid, user paths;
`model.trajectory`)."""
