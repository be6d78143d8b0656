# No experiment logger (the run directory's evaluations.csv and summary.json are still written).
