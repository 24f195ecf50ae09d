"""Jobs and ensembles: the stages, their caches, Dask execution."""
