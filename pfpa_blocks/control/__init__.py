"""Layer ``control``: what the controller computes and what it sees.

* :mod:`~pfpa_blocks.control.controllers` -- the SMC law (Eq 29, corrected) and PIDSMC's action (Eq 30)
* :mod:`~pfpa_blocks.control.linear`      -- operating points, linear models, margins
* :mod:`~pfpa_blocks.control.pid`         -- the classical PID designed on them
* :mod:`~pfpa_blocks.control.estimators`  -- velocity and acceleration estimators, by name
* :mod:`~pfpa_blocks.control.sensing`     -- :class:`SensorSuite`: the sensors and the estimator
* :mod:`~pfpa_blocks.control.registry`    -- every controller once: chains, gains, firmware ids

May import: :mod:`pfpa_blocks.model`.
"""
