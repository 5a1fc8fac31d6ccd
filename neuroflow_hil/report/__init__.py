"""The reproduction report (`neuroflow-hil report`): the paper's Fig. 2 panels, array map and
speed-up tables from a run database and benchmark JSON files, as one self-contained HTML page
(and a PDF printed from it)."""
