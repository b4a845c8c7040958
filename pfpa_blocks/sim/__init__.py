"""Layer ``sim``: the loops, and every way of running them.

* :mod:`~pfpa_blocks.sim.loops`       -- ``closed_loop``: the blocks wired by signal name
* :mod:`~pfpa_blocks.sim.simulate`    -- ``simulate``: the compiled, fast and reference paths
* :mod:`~pfpa_blocks.sim.fast`, :mod:`~pfpa_blocks.sim.continuous`, :mod:`~pfpa_blocks.sim.kernels`
  -- the engines (an evaluation plan; the compiled continuous loop; the numba kernels)
* :mod:`~pfpa_blocks.sim.sampled`, :mod:`~pfpa_blocks.sim.discrete` -- the 1 kHz sampled-data loop
* :mod:`~pfpa_blocks.sim.batch`, :mod:`~pfpa_blocks.sim.sweep` -- many plants and seeds at once
* :mod:`~pfpa_blocks.sim.openloop`, :mod:`~pfpa_blocks.sim.excitation` -- the plant driven by a
  command program (the rig's open-loop mode)
* :mod:`~pfpa_blocks.sim.results`, :mod:`~pfpa_blocks.sim.metrics` -- results and tracking metrics
* :mod:`~pfpa_blocks.sim.experiments`, :mod:`~pfpa_blocks.sim.analysis` -- the paper's
  experiments (Table 5, Figures 6-13) and linear vs nonlinear

May import: :mod:`pfpa_blocks.model`, :mod:`pfpa_blocks.control`.
"""
