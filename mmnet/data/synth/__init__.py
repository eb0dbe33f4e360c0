"""The generators' command line, ``python -m mmnet.data.synth explore|cereal|bottles --out DIR``.

Each dataset's generator lives with the dataset (``mmnet/data/<dataset>/synth/``); what they share sits
one level up, in `mmnet.data.generation` (job pool, generation lock) and `mmnet.data.signals`
(minimum-jerk profiles, bubbles, band noise, impact spectra). Keeping this package to the command line
lets it import every dataset without the datasets importing it back.
"""
