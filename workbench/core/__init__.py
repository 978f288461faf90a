"""The ground every stage stands on: boxes, annotations, the site map, the camera, settings, errors,
safe file input and output, images, and the torch-free detection contract.

Nothing here imports a stage (datasets, training, export, localize) or the application: the import
contracts in pyproject.toml ([tool.importlinter], checked by `make lint`) hold it to that.
"""
