{#- The SVG elements that carry text. Geometry arrives formatted (svg.num), attrs as Markup
    written by svg.py from numbers and its own colours; every label and tooltip is escaped. -#}
{% macro svg(width, height, label, body) -%}
<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {{ width }} {{ height }}" width="{{ width }}" style="max-width:100%;height:auto" role="img" aria-label="{{ label }}" font-family="sans-serif"><title>{{ label }}</title>{{ body }}</svg>
{%- endmacro %}
{% macro text(x, y, s, size, anchor, extra) -%}
<text x="{{ x }}" y="{{ y }}" font-size="{{ size }}" text-anchor="{{ anchor }}"{{ extra }}>{{ s }}</text>
{%- endmacro %}
{% macro shape(tag, attrs, tip) -%}
<{{ tag }} {{ attrs }}>{% if tip %}<title>{{ tip }}</title>{% endif %}</{{ tag }}>
{%- endmacro %}
{% macro group(tip, body) -%}
<g><title>{{ tip }}</title>{{ body }}</g>
{%- endmacro %}
{% macro link(href, body) -%}
<a href="{{ href }}">{{ body }}</a>
{%- endmacro %}
