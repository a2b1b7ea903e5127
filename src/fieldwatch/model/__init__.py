"""The model: the field, the problem, the Riccati evaluator, the necessary conditions, the filter.

Pure mathematics (Lan & Schwager 2014, restated in ``docs/model.md``): no
file formats, no command-line words, no plotting. Nothing here imports
:mod:`fieldwatch.methods` or :mod:`fieldwatch.app`.

- :mod:`.field`: domain, radial basis functions, Gram matrix ``M`` (3)
- :mod:`.inputs`: numbers, vectors and matrices from user input, checked and named
- :mod:`.problem`: the problem's data, validated
- :mod:`.site`: a site's geofence and obstacles (shapely), their signed distances
- :mod:`.team`: a team's geometry: the distances between its robots along a path
- :mod:`.symmetric`: packing of symmetric matrices
- :mod:`.trajectory`: paths ``p(t)``, ``u(t)`` as splines
- :mod:`.riccati`: the evaluator, ``J`` (4)-(5) from a path by the Riccati equation (6)
- :mod:`.riccati_scalable`: the same, at a cost that grows like n² per step
- :mod:`.riccati_piecewise`: the same, knot interval by knot interval (Magnus, Möbius)
- :mod:`.judge`: the one place the evaluator's integrator is chosen, ``evaluate``
- :mod:`.pmp`: the necessary conditions (16) and their Jacobians
- :mod:`.kalman`: discretisation (Van Loan), the Kalman–Bucy filter on readings
- :mod:`.discrete`: the Strang-split discrete filter, one step of (6) (NumPy batched, JAX)
- :mod:`.likelihood`: the readings' exact log-likelihood under (A, Q, R), and its fit
- :mod:`.simulation`: Monte Carlo of the field, the sensor and the filter (Theorem 1)
"""
