# Throughput (target pairs per second of whole-process wall time) against the pair count, from
# the table that bench/scale.sh writes:
#   gnuplot -e "in='scale.tsv'; out='docs/img/scale-throughput.png'" bench/plot_scale.gp
# (shapes="coarsen refine-wide" for other shapes of the table)
if (!exists("in")) in = 'scale.tsv'
if (!exists("out")) out = 'scale-throughput.png'
set terminal pngcairo size 900,640 font ",11"
set output out
set datafile separator "\t"
set key outside bottom center horizontal maxrows 3
set logscale x 2
set logscale y 10
set format x "2^{%L}"
set format y "%.1s%c"
set xlabel "target pairs"
set ylabel "pairs per second (wall clock)"
set grid
set title "qmigrate migrate (SQLite in and out) vs the same relation in numpy (npy in and out)"
if (!exists("shapes")) shapes = "refine refine-any identity"
plot for [i=1:words(shapes)] in using (strcol(1) eq word(shapes, i) ? $3 : NaN):($3/$4) \
       with linespoints lw 2 pt 7 lc i title "qmigrate ".word(shapes, i), \
     for [i=1:words(shapes)] in using (strcol(1) eq word(shapes, i) ? $3 : NaN):($3/$8) \
       with linespoints lw 2 pt 6 dt 2 lc i title "numpy ".word(shapes, i), \
     for [i=1:words(shapes)] in using (strcol(1) eq word(shapes, i) ? $3 : NaN):($3/$5) \
       with linespoints lw 1 pt 1 dt 3 lc i title "qmigrate compute phase ".word(shapes, i)
