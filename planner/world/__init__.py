"""Pure numpy models of the physical world, used by the simulation and sitl_mock only.

The search engines never import this package: in the field there is no ground truth.
"""
