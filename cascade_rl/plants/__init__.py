"""Plant physics: one module per plant, pure tensor functions."""
