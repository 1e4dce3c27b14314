"""What trained runs and evaluated cells say, shared by the grid runner (``grid``) and the
paper's tables and benchmark (``experiments``): the cell cache and code versions
(``cells``), which method a run folder is (``methods``), facts read from run folders
(``training_logs``), and the reports' formatting and provenance (``report``).
"""
