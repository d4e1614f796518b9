"""The benchmarks' own parts: synthetic sequences and their truth, painted failures, scores."""
