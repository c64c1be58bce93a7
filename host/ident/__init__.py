"""Identification (issue 10): from a joint's logged CAN data to the parameter files the firmware
and the plant load. experiments.py designs and runs the experiments over the rig; description.py
is the experiment description a log comes with; logdata.py reads a log with only the DBC and that
description; fit.py estimates the parameters; pipeline.py turns fits into TOML files, the
closed-loop validation and the report; cli.py is `python -m host identify`."""
