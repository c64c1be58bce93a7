"""The firmware's benchmarks (a package for the import contract only)."""
