-- When the robot's runs started (local wall-clock ns), for tasks spread over the week as the
-- robot's own runs are.

with final as (
    select trace, start_ns
    from traces
    where kind = 'robot'
)

select * from final
order by trace
