"""Code both estimators share: dataset reader, checkpoints, shipped-model paths, networks, heatmaps, metrics."""
