"""Layer ``ident``: identifying your own rig from its logs (``docs/identify.md``).

* :mod:`~pfpa_blocks.ident.identify`       -- the fit, its uncertainty and validation
* :mod:`~pfpa_blocks.ident.identify_rig`   -- the standard experiments run on any ``Rig``
* :mod:`~pfpa_blocks.ident.simulated_logs` -- rig logs of a simulated plant
* :mod:`~pfpa_blocks.ident.uncertainty`    -- standard errors of quantised means, Newey-West
* :mod:`~pfpa_blocks.ident.residuals`      -- residual analysis (MATLAB's ``resid``), the structure test
* :mod:`~pfpa_blocks.ident.notes`          -- the identification's warnings, as Python warnings
* :mod:`~pfpa_blocks.ident.cli`            -- ``pfpa identify`` and ``pfpa rig identify``

May import: everything below it, the rig included (it reads and writes rig logs and runs
its experiments on a ``Rig``).
"""
