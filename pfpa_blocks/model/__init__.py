"""Layer ``model``: the rig's physics, once, and the python-control blocks built on it.

* :mod:`~pfpa_blocks.model.numeric` -- where/clip/sqrt that stay Python floats on scalars
* :mod:`~pfpa_blocks.model.physics` -- every equation (geometry, force, stiffness, flow, chamber)
* :mod:`~pfpa_blocks.model.params`  -- Tables 1-4 and the trajectory, in SI, validated
* :mod:`~pfpa_blocks.model.blocks`  -- reference, command filter, valve, plant (``ct.nlsys``)
* :mod:`~pfpa_blocks.model.valve`   -- the valve's spool lag and dead band
* :mod:`~pfpa_blocks.model.sensors` -- the 10-bit ADC, the potentiometer, the pressure sensor

May import: numpy, scipy, python-control; nothing else of the package.
"""
