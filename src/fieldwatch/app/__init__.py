"""The application: scenario files, run directories, the command line, pictures, reports.

It uses :mod:`fieldwatch.model` and :mod:`fieldwatch.methods`; neither of
them imports anything from here.

- :mod:`.scenario`, :mod:`.toml_io`: scenario files (TOML) and the built-ins
- :mod:`.geo`: a scenario's ``[site]``: WGS84 <-> the local plane (pyproj)
- :mod:`.csv_io`: trajectory and readings CSV files
- :mod:`.solve`: a scenario solved with its own settings
- :mod:`.runs`: a saved run read back (:func:`~fieldwatch.app.runs.load_run`)
- :mod:`.simulate`: ``fieldwatch simulate`` and ``estimate``: targets and files
- :mod:`.compare`: baselines and solvers side by side
- :mod:`.random_scenarios`: seeded random scenarios (benchmarks, tests)
- :mod:`.plot`: every picture and the animation
- :mod:`.export`: ``fieldwatch export``: missions (QGroundControl, MAVLink, Nav2), ROS 2
  bags, GeoJSON, CSV; :mod:`.bag_import`: ``fieldwatch import-bag``
- :mod:`.cli`: the ``fieldwatch`` command
"""
