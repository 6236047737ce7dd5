"""matplotlib with the file-only Agg backend, chosen in one place (reports never open a window)."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["matplotlib", "plt"]
