"""Beyond the papers, through the direct model's implicit gradients: calibration of the model from
measured poses with experiment design (`beyond.calibration`) and design optimisation of a robot over a
region of poses (`beyond.design`)."""
