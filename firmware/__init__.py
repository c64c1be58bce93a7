"""The Python beside the C firmware (its generators in tools/, its benchmarks in bench/): a package only
so that the import contract of pyproject.toml covers it. They run as scripts and sit above host:
firmware -> host -> sim_plant, never tests. The C (core/, node/, port/) has no Python."""
