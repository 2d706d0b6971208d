"""Applications on top of every layer: the main-job demo and human play."""
