"""Policy learning: PPO with rsl-rl on the BEV simulator, export, and the held-out quality check.

``config`` (TrainConfig) -> ``train`` (rsl-rl OnPolicyRunner, checkpoints, resume, live figure)
-> ``network`` (the 200 px deployable module, TorchScript and ONNX) -> ``evaluate`` / ``curve``
(held-out generated episodes, time to quality). ``rsl_env`` adapts the simulator to rsl-rl.
Modules import torch and rsl-rl themselves; this package imports nothing heavy.
"""
