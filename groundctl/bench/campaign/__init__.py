"""Campaigns: thousands of independent lockstep flights over the factors a lab meets
(wind, payload, model error, mocap faults), run on Ray, stored one row per flight, and
reported as probabilities of losing control and RMSE distributions per controller.

``spec`` reads a campaign file into flight rows, ``flight`` flies one row, ``store``
keeps the rows as Parquet parts, ``runner`` runs them (Ray or a plain loop), ``report``
turns the store into tables and plots.
"""
