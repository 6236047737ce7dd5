"""pixelpilot: train, evaluate and stress-test deep Q-learning agents that act from camera pixels."""

# Closed standard streams (2>&-) get /dev/null before any file is opened (pixelpilot.core.streams).
import pixelpilot.core.streams  # noqa: F401

# The offscreen GL backend, and triton's LLVM loaded before Mesa's (pixelpilot.core.gl), before anything renders.
import pixelpilot.core.gl  # noqa: F401

# Registers the pixelpilot/* gymnasium ids (string entry points: nothing heavy is imported).
import pixelpilot.worlds  # noqa: F401

__version__ = "0.1.0"
