# paper_fig3_kappa — the kappa sensitivity of the paper's Figures 3 and 4, as one sweep.
#
#   team-control sweep config/sweeps/paper_fig3_kappa.yaml -o runs/paper_fig3_kappa
#
# Dang et al. 2022 compare two runs by hand: Figure 1 (kappa12 = 1.13, kappa13 = 1.15) and
# Figures 3-4 (kappa12 = 1.03, kappa13 = 1.05: weaker attraction, the members spread
# more). This sweep takes the Figure-3 scenario (config/paper_fig3.yaml: the same team,
# tube and safety filter) and varies kappa12 (uav1-uav2) and kappa13 (uav1-uav3) over a
# grid from 0 to 12, kappa23 held at 1.00. The grid's second column and row are the
# paper's own values. Where either kappa reaches 12, or both reach 9, the Riccati
# solution escapes (the -kappa term makes the running weight indefinite): those cells
# are 'ill-posed' rows (exit status 3, the escape time in their error; 24 of the 72),
# and the heat maps say so.
#
# Two seeds, each moving every member's start by up to 0.01 (plan units, the seed's own
# displacement at every grid point): the band in the figures is how much a small start
# error changes each metric.
#
# Look at DIR/figures/summary.png first (closed-loop cost, closest approach, terminal
# error, containment, filter activity, stalls over the grid), then
# DIR/figures/<metric>.png (each metric against kappa12 and kappa13, one line per value of
# the other, the seeds' band, and the heat map), and DIR/results.csv.
scenario: ../paper_fig3.yaml
run: simulate
set:
  # the pair-list form of kappa (docs/interface.md §2) so that one path is one pair
  kappa: [[uav1, uav2, 1.03], [uav1, uav3, 1.05], [uav2, uav3, 1.00]]
vary:
  kappa[0][2]: [0.0, 1.03, 3.0, 6.0, 9.0, 12.0]
  kappa[1][2]: [0.0, 1.05, 3.0, 6.0, 9.0, 12.0]
seeds: 2
jitter: {start: 0.01}
labels:
  kappa[0][2]: κ12 (uav1–uav2)
  kappa[1][2]: κ13 (uav1–uav3)
