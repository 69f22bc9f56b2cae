"""Simulation: the hybrid plant (`hybrid`: flow, guard, impact) and MuJoCo's
(`mujoco_plant`, `mujoco_model`), judged alike by `monitors`; `analysis`: the step-to-step
return map of the closed loop."""
