"""The shell around drrl_core: the ``drrl`` command line and (later) the web playground."""
