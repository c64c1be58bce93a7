"""python -m host.hil.faults: the fault-injection suite (host/hil/faults/suite.py)."""
import sys

from host.hil.faults.suite import main

sys.exit(main())
