"""Command-line tools: design, analyze, report, identify and the param stand-in."""
