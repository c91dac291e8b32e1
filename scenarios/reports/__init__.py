"""What a finished scenario leaves for people to read: data files, figures, summaries, replay and page.

:mod:`.results` writes and reads the per-run CSV and npz, the paper's figures and the
summaries; :mod:`.replay` draws the 3D replay; :mod:`.page` the self-contained browser
report; :mod:`.drawing` draws the figures and views beside the runs; :mod:`.views` holds
what they share (colours, file names); :mod:`.animate_cli` is ``rvm1 animate``.
"""
