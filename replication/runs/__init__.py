"""Training runs as data: specified (:mod:`.spec`), keyed by what decides their numbers
(:mod:`.code_version`), stored atomically (:mod:`.store`), computed on local cores or a
Dask cluster (:mod:`.executors`) and swept (:mod:`.sweep`)."""
