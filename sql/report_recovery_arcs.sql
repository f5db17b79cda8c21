-- The recovery page: per method and arc, traversals recovered, matched to a true traversal, and
-- the median relative weight error of the matched ones (against the truth channel).

with scored as (
    select
        method,
        arc,
        matched,
        abs(weight - true_weight) / true_weight as relative_error
    from recoveries
),

final as (
    select
        method,
        arc,
        count(*) as recovered,
        count(*) filter (where matched) as matched,
        quantile_cont(relative_error, 0.5) filter (where matched) as median_error
    from scored
    group by method, arc
)

select * from final
order by method, arc
