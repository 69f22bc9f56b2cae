"""The model: the compiled RABBIT functions (`generated`: the loader and its checks) and the
robot they make (`robot.Rabbit`). RABBIT's numbers and indices are `rabbit_model`'s."""
