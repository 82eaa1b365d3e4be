"""The bundled ACANet reference trainer: models, loss, thesis metrics, training, evaluation, prediction.

Only `metrics` is importable without torch (numpy/scipy); every other module
needs the `[train]` extra (torch + torchvision).
"""
