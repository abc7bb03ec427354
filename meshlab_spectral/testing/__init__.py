"""Test support shipped with the package (numpy only): :mod:`.synthetic` makes analytic
meshes (spheres, tori, chains of spheres, surfaces of revolution) with known parts and
curvatures, for the tests, the benchmarks and users' own checks."""
