"""What runs produced, as typed records: the comparison's (:mod:`workbench.results.compare`) and the sweep's
(:mod:`workbench.results.sweep`).

Below the packages that make them (``workbench.compare``, ``workbench.sweep``) and the one that draws
them (``workbench.report``), so that none of those imports another for a type.  Light: nothing here
imports the plant, the controller, the simulator or numpy at import time.
"""
