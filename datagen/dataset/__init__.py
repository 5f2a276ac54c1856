"""Datasets: config, presets, rigs, sampling, labels, parts, writer/reader, generate, COCO, estimates."""
