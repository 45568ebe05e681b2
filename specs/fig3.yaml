# Example III.1 / Fig. 3 of the paper: a small nondeterministic transition
# system before and after inserting the obstacle H_new = {6} with Alg. 1.
#
# State count.  The caption says "14 states", but the text names the states
# 0 (the final target state), ..., 13 and 14 (pred(10, 0) = {13, 14}): 15 names.
# Dropping 14 would contradict pred(10, 0) = {13, 14} and the statement that
# both 13 and 14 switch to input 1, so this spec has the 15 states 0..14 (we
# read the caption's "14" as counting 1..14 or as a slip; the text's facts are
# what the example is checked against).
#
# Facts of the text (notes/algorithm-1.md), all honoured:
#   targets {0, 1, 2, 3}; F(10,0) = {6,7}; F(10,1) = {5,6}; pred(6,0) = {9,10};
#   pred(6,1) = {10}; F(9,1) = {4}; pred(10,0) = {13,14};
#   the optimal controller mu steers 13 -> 10 -> 6 with input 0 (mu(13) = mu(10)
#   = 0, and mu(9) = 0 into 6), every state reaches {0,1,2,3} under mu.
#   With H_new = {6}: 10 fails (6 is in F(10,1) too), 9 switches to input 1
#   (F(9,1) = {4}, and 4 keeps its symbol), the wave F = {10} makes 13 and 14
#   switch to input 1, and mu_new steers 13 -> 9 -> 4 -> 0.
# The rest of the figure is not in the text; the transitions below are one
# system that agrees with every fact.  Also pred(10,1) is empty, so no state
# besides 13 and 14 is affected by the second wave.
#
# Costs.  symctl's solver minimizes the worst-case sum of transition costs.
# With unit costs the paths the paper describes would tie (13 -> 9 -> 4 -> 0
# costs 3, like 13 -> 10 -> {6,7} -> target; 9 -> 4 -> 0 costs 2, like
# 9 -> 6 -> 2), and a tie leaves the choice to the solver's tie-breaking.  Two
# transitions are therefore more expensive -- read them as long edges in the
# figure -- so that the optimal mu is unique and is the one of the paper:
#   cost(9, 1) = 3, cost(13, 1) = 2, every other transition costs 1.
# Optimal values (worst case): V = 0 on 0..3; V(4) = V(6) = V(7) = 1;
# V(5) = V(8) = V(9) = V(10) = 2; V(11) = V(12) = V(13) = V(14) = 3; the
# optimal input is 0 everywhere, and the runner-up is at least 1 more.
# scripts/check_specs.py verifies all of this (and Alg. 1's narrative).
symctl: 1
name: fig3
description: >-
  Paper Example III.1 (Fig. 3): 15 states 0..14, inputs 0 (solid arrows) and
  1 (dashed arrows), targets 0..3; insert H_new = {6} with Alg. 1.
kind: finite
states: 15
inputs: 2
transitions:
  0:                       # targets: the loop stops there, no input needed
  1:
  2:
  3:
  4:  {0: [0],     1: [1, 5]}
  5:  {0: [1, 4],  1: [8]}
  6:  {0: [2],     1: [3, 7]}
  7:  {0: [3],     1: [8]}
  8:  {0: [3, 7],  1: [12]}
  9:  {0: [6],     1: [4]}
  10: {0: [6, 7],  1: [5, 6]}
  11: {0: [7, 8],  1: [12]}
  12: {0: [8],     1: [11]}
  13: {0: [10],    1: [9]}
  14: {0: [7, 10], 1: [11, 12]}
targets: [0, 1, 2, 3]
cost:
  9: {1: 3}
  13: {1: 2}
