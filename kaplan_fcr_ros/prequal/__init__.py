"""The prequalification programme: run a set of tests, score them, summarise and report."""
