"""The closed loop every layer shares, below the paper's study: one period at a time through the
plant, the drivers and the actuation delay (closed_loop.py: run_loop, the setpoints, the result),
the same loop compiled for batch work (batch.py, bit for bit), the delay line both use
(delay.py), the one setup of every robot (runs.py). The HIL, the
identification, the sweeps, the PIL and the paper's study (host.study) all run through it."""
