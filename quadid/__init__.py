"""quadid: the command line and the end-to-end pipeline over :mod:`ident` and :mod:`reach`."""
