"""The validation suite (`sphcli validate`, `make validate`): each benchmark runs shipped
cases through the normal run path and compares them with experiments and analytic
solutions, writing report.md, metrics.json and PNG plots.

  analytic.py        reference solutions and the Martin & Moyce (1952) data
  common.py          running a case, a benchmark's result (metrics, bounds), plot helpers
  dam_break.py       2D dam break vs Martin & Moyce, at two or three resolutions
  dam_break_3d.py    3D dam break vs the 2D run and the experiment
  dam_break_gate.py  the column released by a lifted gate, at several gate speeds
  hydrostatic.py     hydrostatic tank: pressure profile error
  viscous.py         Poiseuille and Couette start-up: velocity profiles vs the series
  taylor_green.py    Taylor-Green vortex: kinetic-energy decay and velocity errors
  runner.py          runs them in turn and writes the report
"""
