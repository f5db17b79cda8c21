-- Training sets of the per-arc regression trees (paper section 4): one row per traversal event
-- of every arc with at least $min_events traversal events; sparser arcs are left out.
-- Features as the trees take them: ct_s (seconds since midnight), day_of_week (0 Sunday),
-- speed_cm_s, prior_arc (-1 none), goal, year, month, date (day of month).
-- sample_weight = support_share (the share of the Viterbi paths reaching past the traversal that
-- found it: support counts alone would favour traversals early in a trace), times an age weight
-- 0.5 ^ (age_days / $half_life_days) when $half_life_days is not null (null: all data equal).
-- age_days counts back from the newest traversal in the table. Rows sorted for reproducible fits.

-- The columns are listed once, in the output's order; exit_ns only dates the rows.
with traversals as (
    select
        arc,
        trace,
        event,
        weight,
        exit_ns,
        ct_s,
        day_of_week,
        speed_cm_s,
        prior_arc,
        goal,
        year,
        month,
        date,
        support,
        support_share
    from stg_traversals
),

arc_counts as (
    select
        arc,
        count(*) as arc_events
    from traversals
    group by arc
),

kept as (
    select traversals.*
    from traversals
    inner join arc_counts on traversals.arc = arc_counts.arc
    where arc_counts.arc_events >= $min_events
),

newest as (
    select max(exit_ns) as newest_ns
    from traversals
),

aged as (
    select
        kept.*,
        (newest.newest_ns - kept.exit_ns) / 86400e9 as age_days
    from kept
    cross join newest
),

final as (
    select
        * exclude (exit_ns),
        support_share * case
            when $half_life_days::double is null then 1.0
            else pow(0.5, age_days / $half_life_days::double)
        end as sample_weight
    from aged
)

select * from final
order by arc, trace, event
