"""The study report, ``duel2d-league report STUDY``: Tables 2 and 3 and the figures of docs/model.md §4.

It reads a study directory (study.studydir) and writes ``REPORT.md`` and its PNG figures
into it (study.report.markdown):

- Table 2: per method, the final win rate (mean of each seed's last 10 evaluation points)
  over seeds: mean, 95% t-interval, SD (ddof=1), number of seeds;
- Table 3: each method against ``ppo`` on seed-paired final win rates (paired by seed
  number): two-sided Wilcoxon signed-rank test, Cohen's d_z, stars; Table 3b the same for
  each VBRS variant (fixed beta, the beta_max sweep) against dynamic ``vbrs``;
- the aggregate view (rliable): IQM and probability of improvement over ``ppo``;
- Table 4: learning speed (areas under the win-rate curve, episodes to 0.5 / 0.8 / 0.95) and
  Table 5: final draw rate and J_hat, each against ``ppo`` as in Table 3;
- the dynamic schedule: mean c_k and beta_k / beta_max of each dynamic-VBRS group;
- the wall time of each method's runs;
- figures: win-rate curves (mean and 95% t-interval band over seeds) against training
  episodes, zooms of the first and last 4,000 episodes (a fifth of the run when runs are
  shorter than the paper's 20,000, at least three evaluation points), beta of dynamic VBRS,
  the beta_max sweep, J_hat. Table 4's and the schedule's "first episodes" are the first
  zoom's window, so that tables and figures speak of the same episodes.

A partial study is reported as far as it goes: missing methods and seeds are named, runs
that have not reached their last evaluation are left out of tables and figures (and
named), and a test without at least two paired seeds is skipped with its reason. A damaged
run (agents/run/rundir.py says what damage is: a rate outside [0, 1], rates that do not sum to 1,
a row cut short, ...) is another matter: the report refuses the study, naming each damaged
file and line, unless ``--skip-damaged`` leaves those runs out, which the report then says.

One module per job: window (the early and late windows), tables (Tables 2, 3, 3b, 5, the
schedule, wall time), aggregate (rliable), speed (Table 4), figures, markdown (REPORT.md), and
crossplay (CROSSPLAY.md and the cross-play heatmap, of study.crossplay's games); study.text holds
the wording they share. The study directory they read is study.studydir's. Its subcommands are in
study.cli.report and study.cli.study.
"""

from study.report.markdown import write_report

__all__ = ["write_report"]
