"""Reporting: the table, heatmaps and tracking of a sweep or multirun (:mod:`.report`) and the
console text of the commands (:mod:`.console`). Nothing here computes a figure."""
