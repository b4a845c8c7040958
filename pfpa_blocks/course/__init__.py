"""Layer ``course``: the tools the lab notebooks use beyond the package's API.

* :mod:`~pfpa_blocks.course.tuning` -- the tuning panels of labs 03 and 04 (ipywidgets)

May import: :mod:`pfpa_blocks.model`, :mod:`pfpa_blocks.control`, :mod:`pfpa_blocks.sim`.
"""
