"""On-demand benchmarks of tcbf-drake (``python -m benchmarks``); see ``__main__.py``."""
