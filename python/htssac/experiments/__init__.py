"""Experiments: many runs planned, trained, kept and reported together.

:mod:`.sweep` trains method × seed × terrain runs on Ray (started or joined by
:mod:`.cluster`); :mod:`.campaign` plans a sweep from a ``campaign.toml``; :mod:`.store`
keeps the small results of finished runs under git; :mod:`.report` compares runs
(``htssac compare``); :mod:`.results` writes ``docs/results.md`` from every campaign's
report.
"""
