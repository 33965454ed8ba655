"""The plots' shared marks: one style for a track's start and one for its
goal, in every image plot (the mission's and the free camera's image
trajectories, the figures built on them), and the servo window, desired
values and limits of the time-series figures (uam_drake/analysis/
paper_figures.py). Matplotlib keyword arguments; imports nothing."""

# An open circle at a track's first point.
START_STYLE = dict(marker="o", ls="none", ms=6, mfc="none", mew=1.4)
# A cross at the goal (the image at the desired pose).
GOAL_STYLE = dict(marker="x", ls="none", ms=8, mew=1.8)

# The servo window shaded behind a time series (axvspan keywords).
SERVO_BAND = dict(color="0.9", zorder=0)
# A desired value (a horizontal line).
DESIRED_STYLE = dict(color="k", ls="--", lw=0.8)
# A limit (a horizontal line).
LIMIT_STYLE = dict(color="C3", ls=":", lw=1.2)
