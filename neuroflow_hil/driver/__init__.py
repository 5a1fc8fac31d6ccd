"""The backend-independent driver layer: the `Chip` interface, board limits, URL registry."""
