"""The command line's own commands beyond the campaigns (``python -m pipeline <command> key=value ...``): file
in, files out. Orchestration, not physics: they read and write files and use the campaign's cache, over the
numerical core; the core imports none of them."""
