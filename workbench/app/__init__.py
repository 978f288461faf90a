"""The application on top of the stages: the ``lwb`` command line, the end-to-end pipeline
(``lwb report``), the demo, and the report with its figures.

It may import every stage; no stage imports it (pyproject.toml [tool.importlinter], `make lint`).
"""
