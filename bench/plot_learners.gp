# Final greedy reward minus the old controller's, by arrival rate, for each learning rule on the
# migrated crossroad start (docs/results.md, "The learning rules after the upgrade"), from a
# table of the rules' final greedy rewards and 95% half-widths (bench/learners-results.tsv, the
# figures of bench/learners.sh runs):
#   gnuplot -e "in='bench/learners-results.tsv'; out='docs/img/learners-final-greedy.png'" \
#     bench/plot_learners.gp
# and the paper-scale run (bench/learners-paper-results.tsv):
#   gnuplot -e "in='bench/learners-paper-results.tsv'; out='docs/img/learners-paper-final-greedy.png'; \
#     rules='q-learning proven-tiles'; colors='#9400d3 #000000'; \
#     note=\"off scale at 0.5:\\nq-learning -554\"; \
#     heading='final greedy minus the old controller (20-50 runs x 40 000 episodes, 95% CI)'" \
#     bench/plot_learners.gp
if (!exists("in")) in = 'learners-results.tsv'
if (!exists("out")) out = 'learners-final-greedy.png'
if (!exists("heading")) heading = "final greedy reward minus the old controller's (4 runs x 4000 episodes, 95% CI)"
set terminal pngcairo size 900,560 font ",11"
set output out
set datafile separator "\t"
set key outside right top
set xlabel "arrival rate per lane and step"
set ylabel "final greedy - old controller"
set xrange [0.05:0.55]
set yrange [-250:150]
set grid
set title heading
if (!exists("rules")) rules = "q-learning prior-tiles guarded guarded-tiles proven-tiles"
if (!exists("colors")) colors = "#9400d3 #009e73 #56b4e9 #e69f00 #000000"
# Points below the plot's range (Q-learning and prior-tiles drift at 0.5) are named at its edge.
if (!exists("note")) note = "off scale at 0.5:\nq-learning -552\nprior-tiles -747"
set label 1 note at 0.43,-200 font ",10"
# Each rule's points are shifted a little along x so that the error bars do not hide each other.
shift(i) = (i - 3) * 0.006
plot 0 with lines lc "black" lw 1 notitle, \
     for [i=1:words(rules)] in using (strcol(1) eq word(rules, i) ? $2 + shift(i) : NaN):($3 - $5):4 \
       with yerrorlines lw 2 pt 7 lc rgb word(colors, i) title word(rules, i)
