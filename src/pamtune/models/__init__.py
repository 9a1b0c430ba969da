"""Physics models: McKibben geometry, gas, muscle tension, valves, PWM and loads.

Each function is one equation of the thesis (cited in its docstring), written with NumPy ufuncs
only, so that the *same* function works on scalars or NumPy arrays in Python and is compiled,
unchanged, into the simulator's kernels (see :mod:`pamtune.sim.kernels`). SI units throughout.
"""
