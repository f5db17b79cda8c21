-- Per-cell blockage seen in ingested grid traces, one row per (map, k, row, col).
-- Reads the steps and beliefs views of a data root (pipeline.formats.db.connect: the compacted layer).
-- map_sizes (name, height, width) is a table the caller registers: a grid belief state is the
-- agent's cell row * width + col, and each step's window (rows of . and # joined by '/') is
-- centred on it. seen: observations of the cell; blocked: of those, how many saw it blocked;
-- traces: how many traces saw it.

with grid_steps as (
    select
        trace,
        step,
        replace("window", '/', '') as cells,
        json_extract_string(extra, '$.map') as map,
        cast(json_extract(extra, '$.K') as integer) as k
    from steps
    where "window" is not null
),

poses as (
    select trace, step, state
    from beliefs
    where prob = 1.0
),

observations as (
    select
        s.trace,
        s.map,
        s.k,
        s.cells,
        m.height,
        m.width,
        p.state // m.width as r,
        p.state % m.width as c,
        cast(round(sqrt(length(s.cells))) as integer) as side
    from grid_steps as s
    inner join poses as p on s.trace = p.trace and s.step = p.step
    inner join map_sizes as m on s.map = m.name
),

cells as (
    select
        trace,
        map,
        k,
        height,
        width,
        r - side // 2 + i // side as row,
        c - side // 2 + i % side as col,
        substr(cells, i + 1, 1) = '#' as is_blocked
    from (select *, unnest(range(side * side)) as i from observations)
)

select
    map,
    k,
    row,
    col,
    count(*) as seen,
    sum(is_blocked::integer) as blocked,
    count(distinct trace) as traces
from cells
where row between 0 and height - 1 and col between 0 and width - 1
group by map, k, row, col
order by map, k, row, col
