"""References that no run uses: the former written-out two-link plant (two_link.py) and its
numpy rigid-body terms (rigid_body.py), kept so the tests and the bench can hold the one n-joint
plant (sim_plant.plant) to them, bit for bit and in speed."""
