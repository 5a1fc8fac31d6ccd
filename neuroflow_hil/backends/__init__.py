"""One small module per chip backend, each registered by URL scheme."""
