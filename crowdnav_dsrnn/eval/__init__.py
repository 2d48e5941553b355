"""Evaluation: the paper's protocol (test cases, metrics, summaries), episode recording, the report."""
