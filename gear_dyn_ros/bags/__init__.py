"""Bags (a sample source): MCAP writer, streaming reader, segmentation, reindexing."""
