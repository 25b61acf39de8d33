"""Reporting: the paper's printed values, Table 1 beside ours, the report and the figures."""
