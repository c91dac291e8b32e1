"""Parameter studies: Monte Carlo perturbations and gain grids over a scenario's run, serial or on Dask.

:mod:`.study` (:func:`~.study.run_sweep`, ``rvm1 sweep``) ties together the sweep file
(:mod:`.design`), its points as runnable specs (:mod:`.backend`), their execution
(:mod:`.execute`) in the processes of :mod:`.workers` (the local Dask cluster, a
scheduler's check), the result table and journal (:mod:`.table`), what a resume compares
(:mod:`.inputs`) and the summary (:mod:`.summary`); :mod:`.cli` is the command line.
"""
