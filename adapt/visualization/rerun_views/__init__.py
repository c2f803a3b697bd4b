"""Every rerun call of the project (``adapt inspect`` and ``adapt route localize --rerun``):
the entity layout, the logging of each view and the default blueprints. Inputs are plain
arrays and strings; ``adapt.inspect.record`` and ``adapt.routes.recording`` decide what
to show. ``stream`` opens and serves recordings, ``images`` draws photos, patch maps and
legends, ``plots`` the route, matrix, table and charts, ``sequence`` matching along the route
and the score thresholds, ``blueprints`` the layouts.

Timelines: ``query`` orders the shown queries failures first (0 = the first failure, where a
paused viewer opens), ``frame`` is the query frame id (route order); compare mode shows only
disagreements, on ``query`` = frame id. Localisations add ``time``, seconds from the first
query frame's timestamp. Every photo panel has data at every logged query (a grey stand-in
where it has no photo), so none is blank where the viewer opens.

Entity paths:

    query/image, top1/image, truth/image        photos at their own aspect ratio
    {query,top1}/image/network_input            the centre crop the network saw
    {query,top1}/image/assignment               arg-max cluster per patch (SALAD family)
    {query,top1}/dustbin | {query,top1}/attention (+ /colorbar)   heat map per patch
    retrieved/{r}/image (+ /border) | {run}/retrieved/{r}/image   top-K, green/red border, label
    table/{frame,correct_at_1,...,seq_correct_at_1,seq_top1_score}  one row per query
    scalars/correct/{single_frame,sequence}, scalars/{first_positive_rank,margin}
    scores/{single_frame,sequence}/{top1,threshold}   top-1 scores and the threshold line
    compare/only_right/{run}
    route/{database,queries,top1,axes}, geo/{database,queries}                   static
    similarity/{matrix,truth,colorbar,trajectory}, belief/{matrix,colorbar,trajectory}   static
    route/current, similarity/{current,drive}, belief/current                 follow the query
    legend/{clusters,runs}/{swatches,labels}, recall[/{run}], run, compare/summary   static
"""

from adapt.visualization.rerun_views.blueprints import (
    compare_blueprint,
    localize_blueprint,
    one_view_blueprints,
    plain_contents,
    score_range,
    single_blueprint,
)
from adapt.visualization.rerun_views.images import (
    cluster_colour,
    log_annotations,
    log_colour_bar,
    log_legend,
    log_missing_photo,
    log_patch_maps,
    log_photo,
)
from adapt.visualization.rerun_views.plots import (
    MAX_MATRIX_SIDE,
    log_axes,
    log_compare_counts,
    log_compare_styles,
    log_map_route,
    log_map_top1,
    log_markdown,
    log_matrix,
    log_query_row,
    log_recall,
    log_route,
    log_route_current,
    log_series_styles,
    log_similarity,
    log_similarity_current,
    log_verdict_styles,
    log_verdicts,
    matrix_step,
    ticks,
)
from adapt.visualization.rerun_views.sequence import (
    BELIEF_FLOOR,
    log_belief,
    log_belief_current,
    log_drive,
    log_score,
    log_score_styles,
    log_trajectory,
)
from adapt.visualization.rerun_views.stream import (
    close,
    entity_part,
    free_port,
    open_recording,
    serve,
    set_clock,
    set_query,
    viewer_command,
)
from adapt.visualization.rerun_views.style import BLUE, CYAN, GREEN, GREY, HEAT, INK, ORANGE, RED, RUN_COLOURS, SEQ_TABLE, TABLE

__all__ = [
    "BELIEF_FLOOR",
    "BLUE",
    "CYAN",
    "GREEN",
    "GREY",
    "HEAT",
    "INK",
    "MAX_MATRIX_SIDE",
    "ORANGE",
    "RED",
    "RUN_COLOURS",
    "SEQ_TABLE",
    "TABLE",
    "close",
    "cluster_colour",
    "compare_blueprint",
    "entity_part",
    "free_port",
    "localize_blueprint",
    "log_annotations",
    "log_axes",
    "log_belief",
    "log_belief_current",
    "log_colour_bar",
    "log_compare_counts",
    "log_compare_styles",
    "log_drive",
    "log_legend",
    "log_map_route",
    "log_map_top1",
    "log_markdown",
    "log_matrix",
    "log_missing_photo",
    "log_patch_maps",
    "log_photo",
    "log_query_row",
    "log_recall",
    "log_route",
    "log_route_current",
    "log_score",
    "log_score_styles",
    "log_series_styles",
    "log_similarity",
    "log_similarity_current",
    "log_trajectory",
    "log_verdict_styles",
    "log_verdicts",
    "matrix_step",
    "one_view_blueprints",
    "open_recording",
    "plain_contents",
    "score_range",
    "serve",
    "set_clock",
    "single_blueprint",
    "set_query",
    "ticks",
    "viewer_command",
]
