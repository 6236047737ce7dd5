"""The bottom layer: errors, atomic I/O, observation-batch helpers, declared metrics, number parsing.

Everything in pixelpilot may import ``core``; ``core`` imports no other pixelpilot package.
"""
