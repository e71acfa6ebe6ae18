"""Many runs: sweeps over scenario keys (their plan, execution and table) and the
robustness of a learned schedule over drawn cars.
"""
