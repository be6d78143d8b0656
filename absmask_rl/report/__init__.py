"""The report of a sweep (``report.py``): the paper's figures and tables from run directories."""
