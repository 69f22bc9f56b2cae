"""Gaits at run time: a gait file (`gait.Gait`), the gait libraries and their crouched
families (`library`), and the step planners that hand the controller each step's gait
(`planner`). The JSON files beside them are written by gaitopt/ (`make gait`, ...)."""
