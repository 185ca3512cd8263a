"""Robbit analysis: bag analysis (speed, impulse per distance, gait, cube comparison, plots), bag
replay, online gait metrics, the return map, fixed points, stability and parameter sweeps.
"""
