"""Physics core: material data, scanner description, shell and finite-element models.

No module here imports a middleware: the physics is usable without ROS.
"""
