"""The repository's nbconvert configuration: read by mkdocs-jupyter when ``make docs``
executes the labs (the Makefile puts this folder on JUPYTER_CONFIG_PATH). The kernels it
starts get CurveZMQ keys, as in ``make labs`` (jupyter_server_config.py), so none warns
that it runs over TCP without encryption."""
c = get_config()  # noqa: F821 (defined by traitlets when it loads this file)
c.KernelManager.transport_encryption = "auto"
