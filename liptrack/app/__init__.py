"""The applications: a whole input tracked with its outputs (session), bake, batches, the live
link, the command line."""
