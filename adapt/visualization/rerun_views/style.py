"""The colours and names every view shares."""

GREEN, RED, GREY, ORANGE, BLUE = (40, 200, 80), (230, 50, 50), (150, 150, 150), (250, 150, 30), (80, 140, 230)
CYAN = (60, 210, 230)
INK = (70, 70, 70)  # axis and label colour: a label's box takes it, its text stays readable on either theme
HEAT = "inferno"
# each compared run's one colour, in its line, its bars and the legend that names it
RUN_COLOURS = (BLUE, (240, 160, 40))
# the query table's columns; the sequence ones where the run matched along the route
TABLE = ("frame", "correct_at_1", "first_true_rank", "top1_similarity", "margin")
SEQ_TABLE = ("seq_correct_at_1", "seq_top1_score")
