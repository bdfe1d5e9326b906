"""The README and docs/ against what they describe: links, pictures, node tables, measured figures.

- Every relative link and image path in README.md and docs/**/*.md exists, and a link's `#anchor` names a
  heading of the page it points to (GitHub's heading slugs).
- Every table marked `<!-- interface: NODE ... -->` names each topic, service and client the node's code
  creates with a literal name; every table marked `<!-- parameters: NODE ... -->` lists, over all such
  tables of a node, exactly the parameters the node declares, each with its default as the code has it
  (a float written with a decimal point, rounded to the digits shown).
- Tables and captions marked `<!-- figures: ... -->` hold the figures of docs/figures/data.json, which
  scripts/make_doc_figures.py draws; that file's borrowed figures agree with the model record; the
  script writes every picture the docs show, and the committed pictures are what it writes.
"""
import ast
import importlib
import json
import pathlib
import re
import subprocess
import sys
from typing import Dict, List, Set, Tuple

import pytest
import yaml

from conftest import ROOT

PAGES = [ROOT / 'README.md'] + sorted((ROOT / 'docs').rglob('*.md'))
FIGURES = ROOT / 'docs' / 'figures'
DATA = json.loads((FIGURES / 'data.json').read_text())
RECORD = json.loads((ROOT / 'siamtpn_core' / 'data' / 'siamtpn_default.json').read_text())
# Pages another engineer writes: linked before they exist (their own issue adds them).
PENDING = {ROOT / 'docs' / 'console_manual_control.md'}

# node -> (modules whose DEFAULTS it declares, modules whose create_* calls give its interface)
NODES: Dict[str, Tuple[Tuple[str, ...], Tuple[str, ...]]] = {
    'tracker_node': (('siamtpn_ros.tracking.tracker_parameters',),
                     ('siamtpn_ros/tracking/tracker_node.py',)),
    'ptz_controller_node': (('siamtpn_ros.ptz.ptz_controller_node',),
                            ('siamtpn_ros/ptz/ptz_controller_node.py',)),
    'ptz_sim_node': (('siamtpn_ros.ptz.ptz_sim_node',), ('siamtpn_ros/ptz/ptz_sim_node.py',)),
    'operator_console': (('siamtpn_ros.console.operator_console',),
                         ('siamtpn_ros/console/operator_console.py',)),
    'mavlink_gimbal_bridge': (('siamtpn_ros.bridges.bridge_node:COMMON_DEFAULTS',
                               'siamtpn_ros.bridges.mavlink_gimbal_bridge'),
                              ('siamtpn_ros/bridges/bridge_node.py',
                               'siamtpn_ros/bridges/mavlink_gimbal_bridge.py')),
    'onvif_ptz_bridge': (('siamtpn_ros.bridges.bridge_node:COMMON_DEFAULTS',
                          'siamtpn_ros.bridges.onvif_ptz_bridge'),
                         ('siamtpn_ros/bridges/bridge_node.py', 'siamtpn_ros/bridges/onvif_ptz_bridge.py')),
}
CREATORS = ('create_publisher', 'create_subscription', 'create_service', 'create_client')


def _text(page: pathlib.Path) -> str:
    """The page without its fenced code blocks (links and tables live outside them)."""
    return re.sub(r'```.*?```', '', page.read_text(), flags=re.S)


def slug(heading: str) -> str:
    """GitHub's anchor for a Markdown heading."""
    text = re.sub(r'[^\w\- ]', '', heading.strip().lower())
    return text.replace(' ', '-')


def anchors(page: pathlib.Path) -> Set[str]:
    found, counts = set(), {}
    for heading in re.findall(r'^#{1,6} (.+)$', _text(page), re.M):
        base = slug(heading)
        n = counts.get(base, 0)
        counts[base] = n + 1
        found.add(base if n == 0 else f'{base}-{n}')
    return found


def links(page: pathlib.Path) -> List[str]:
    text = re.sub(r'`[^`\n]*`', '', _text(page))
    targets = re.findall(r'!?\[[^\]]*\]\(([^)\s]+)(?:\s+"[^"]*")?\)', text)
    targets += re.findall(r'<img[^>]+src="([^"]+)"', text)
    return [t for t in targets if not re.match(r'[a-z][a-z0-9+.-]*:', t)]  # not http:, mailto:, ...


@pytest.mark.parametrize('page', PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_and_image_exists(page: pathlib.Path) -> None:
    broken = []
    for target in links(page):
        path, _, anchor = target.partition('#')
        destination = (page.parent / path).resolve() if path else page
        if destination in PENDING:
            continue
        if not destination.exists():
            broken.append(f'{target}: no such file')
        elif anchor and destination.suffix == '.md' and anchor not in anchors(destination):
            broken.append(f'{target}: no heading #{anchor} in {destination.relative_to(ROOT)}')
    assert not broken, f'{page.relative_to(ROOT)}: ' + '; '.join(broken)


def test_every_docs_page_is_linked_from_the_readme_or_another_page() -> None:
    linked = {ROOT / 'README.md'}
    for page in PAGES:
        for target in links(page):
            linked.add((page.parent / target.partition('#')[0]).resolve())
    orphans = [str(p.relative_to(ROOT)) for p in PAGES if p not in linked]
    assert not orphans, f'pages no page links to: {orphans}'


def test_the_readme_is_a_front_door() -> None:
    assert len((ROOT / 'README.md').read_text().splitlines()) <= 300


def _tables(marker: str) -> Dict[str, List[List[List[str]]]]:
    """node -> its marked tables (rows of cells, header and rule left out), over README and docs."""
    out: Dict[str, List[List[List[str]]]] = {}
    for page in PAGES:
        for names, body in re.findall(rf'<!-- {marker}: ([^>]*?) -->\n((?:\|.*\n?)+)', page.read_text()):
            rows = [[c.strip() for c in line.strip().strip('|').split('|')] for line in body.splitlines()[2:]]
            for name in names.split():
                out.setdefault(name, []).append(rows)
    return out


def _declared(node: str) -> Dict[str, object]:
    """The parameters a node declares, with their defaults, from the code's own DEFAULTS."""
    declared: Dict[str, object] = {}
    for spec in NODES[node][0]:
        module_name, _, attribute = spec.partition(':')
        module = importlib.import_module(module_name)
        defaults = getattr(module, attribute or 'DEFAULTS')
        for name, value in defaults.items():
            declared[name] = value[0] if isinstance(value, tuple) else value
    if node == 'tracker_node':
        calls = []

        class Recorder:
            def declare_parameter(self, name, default, descriptor=None):
                calls.append((name, default))
        importlib.import_module('siamtpn_ros.tracking.tracker_parameters').declare(Recorder())
        declared = dict(calls)
    for path in NODES[node][1]:  # parameters declared one by one, outside DEFAULTS
        for call in ast.walk(ast.parse((ROOT / path).read_text())):
            if isinstance(call, ast.Call) and getattr(call.func, 'attr', '') == 'declare_parameter' \
                    and call.args and isinstance(call.args[0], ast.Constant):
                declared.setdefault(call.args[0].value, '(declared in code)')
    return declared


def _documented_value_matches(text: str, default) -> bool:
    if default is None:
        return text == '(unset)'
    value = yaml.safe_load(text)
    if isinstance(default, bool) or isinstance(default, (str, list)):
        return value == default and type(value) is type(default)
    if isinstance(default, int):
        return type(value) is int and value == default
    if isinstance(default, float):
        digits = len(text.split('.')[1]) if '.' in text else None
        return isinstance(value, float) and digits is not None and abs(value - default) <= 0.5 * 10 ** -digits
    return False


@pytest.mark.parametrize('node', sorted(NODES))
def test_parameter_tables_match_the_declarations(node: str) -> None:
    tables = _tables('parameters').get(node)
    assert tables, f'no table marked <!-- parameters: {node} --> in README.md or docs/'
    documented: Dict[str, str] = {}
    for rows in tables:
        for cells in rows:
            names, values = re.findall(r'`([^`]+)`', cells[0]), re.findall(r'`([^`]*)`', cells[1])
            assert len(names) == len(values), f'{node}: {cells[0]} has {len(values)} defaults'
            for name, value in zip(names, values):
                assert name not in documented, f'{node}: {name} documented twice'
                documented[name] = value
    declared = _declared(node)
    assert sorted(documented) == sorted(declared), (
        f'{node}: undocumented {sorted(set(declared) - set(documented))}, '
        f'not declared {sorted(set(documented) - set(declared))}')
    wrong = [f'{name}: documented {documented[name]!r}, declared {declared[name]!r}' for name in declared
             if not _documented_value_matches(documented[name], declared[name])]
    assert not wrong, f'{node}: ' + '; '.join(wrong)


def _interface(node: str) -> Set[str]:
    """Names the node's code gives create_publisher/subscription/service/client literally."""
    names = set()
    for path in NODES[node][1]:
        for call in ast.walk(ast.parse((ROOT / path).read_text())):
            if isinstance(call, ast.Call) and getattr(call.func, 'attr', '') in CREATORS \
                    and len(call.args) > 1:
                topic = call.args[1]
                if isinstance(topic, ast.Constant) and isinstance(topic.value, str):
                    names.add(topic.value)
                elif isinstance(topic, ast.JoinedStr):
                    names.add(''.join(p.value if isinstance(p, ast.Constant) else f'<{ast.unparse(p.value)}>'
                                      for p in topic.values))
    return names


@pytest.mark.parametrize('node', sorted(NODES))
def test_interface_tables_name_every_topic_and_service(node: str) -> None:
    tables = _tables('interface').get(node)
    assert tables, f'no table marked <!-- interface: {node} --> in README.md or docs/'
    documented = {name for rows in tables for cells in rows for name in re.findall(r'`([^`]+)`', cells[1])}
    missing = sorted(_interface(node) - documented)
    assert not missing, f'{node} creates {missing}, which its interface table does not name'


def _figure_blocks(name: str) -> List[str]:
    """The text that follows each `<!-- figures: NAME -->` marker, up to the next blank line."""
    found = []
    for page in PAGES:
        found += re.findall(rf'<!-- figures: {name} -->\n(.*?)(?:\n\n|\Z)', page.read_text(), re.S)
    assert found, f'no <!-- figures: {name} --> in README.md or docs/'
    return found


def test_per_sequence_table_is_the_figure_data() -> None:
    section = DATA['per_sequence_auc']
    series = list(section['series'].values())
    (block,) = _figure_blocks('per_sequence_auc')
    rows = [[c.strip() for c in line.strip('|').split('|')] for line in block.splitlines()[2:]]
    assert [r[0].split(' ')[0] for r in rows] == section['six'] + section['held_out']
    for cells in rows:
        sequence = cells[0].split(' ')[0]
        assert [float(c) for c in cells[1:]] == [s[sequence] for s in series], sequence


def test_nanotrack_per_sequence_figures_are_the_records() -> None:
    nanotrack = DATA['per_sequence_auc']['series']['NanoTrack v2']
    comparisons = RECORD['fine_tuned_from']['comparisons']
    recorded = {r['sequence']: r['auc'] for key in ('eval_final_six', 'eval_old_heldout')
                for r in comparisons[key]['per_sequence'] if r['tracker'] == 'NanoTrack v2'}
    assert nanotrack == {s: round(recorded[s], 2) for s in nanotrack}


def test_accuracy_against_speed_caption_holds_every_point() -> None:
    (caption,) = _figure_blocks('accuracy_vs_fps')
    caption = ' '.join(caption.split())
    section = DATA['accuracy_vs_fps']
    assert section['cpu'] in caption and section['measured'] in caption
    for point in section['points']:
        assert f"{point['tracker']}: {point['six']:.3f} / {point['held_out']:.3f} at {point['fps']:g} FPS" \
            in caption, point


def test_accuracy_points_come_from_the_compare_runs(tmp_path: pathlib.Path) -> None:
    def summary(rows):
        return {'overall': [{'tracker': t, 'auc': 0.0, 'auc_starts': a, 'fps': f} for t, a, f in rows]}
    six, held = tmp_path / 'six.json', tmp_path / 'held.json'
    six.write_text(json.dumps(summary([('SiamTPN (robust)', 0.61234, 90.0), ('CSRT', 0.5, 30.0)])))
    held.write_text(json.dumps(summary([('CSRT', 0.4, 36.0), ('SiamTPN (robust)', 0.4449, 86.0)])))
    data = tmp_path / 'data.json'
    data.write_text(json.dumps(DATA))
    subprocess.run([sys.executable, str(ROOT / 'scripts' / 'make_doc_figures.py'), '--out', str(tmp_path),
                    '--data', str(data), '--accuracy-from', str(six), str(held),
                    '--label', 'SiamTPN (robust)=SiamTPN', 'CSRT=CSRT'], check=True, capture_output=True,
                   timeout=300)
    assert json.loads(data.read_text())['accuracy_vs_fps']['points'] == [
        {'tracker': 'SiamTPN', 'six': 0.612, 'held_out': 0.445, 'fps': 88},
        {'tracker': 'CSRT', 'six': 0.5, 'held_out': 0.4, 'fps': 33}]
    assert (tmp_path / 'accuracy_vs_fps.png').stat().st_size > 0


def test_experiment_tables_are_the_figure_data() -> None:
    for run, expected in DATA['experiments']['runs'].items():
        (block,) = _figure_blocks(f'experiments {run}')
        rows = [[c.strip() for c in line.strip('|').split('|')] for line in block.splitlines()[2:]]
        assert [(r[0], *map(float, r[1:])) for r in rows] == \
            [(e['weights'], e['six'], e['held_out'], e['all']) for e in expected], run
    shipped = DATA['experiments']['shipped']
    footing = ' '.join((ROOT / 'docs' / 'experiments.md').read_text().split())
    assert f"**{shipped['six']:.3f} / {shipped['held_out']:.3f} / {shipped['all']:.3f}**" in footing


def test_speed_figures_are_the_speed_tables() -> None:
    text = (ROOT / 'docs' / 'speed.md').read_text()
    names = {'torch fp32': ('torch', 'fp32'), 'onnxruntime fp32': ('onnxruntime', 'fp32'),
             'onnxruntime int8': ('onnxruntime', 'int8'), 'openvino fp32': ('openvino', 'fp32'),
             'openvino int8': ('openvino', 'int8'), 'openvino bf16': ('openvino', 'bf16'),
             'amx bf16': ('amx', 'bf16'), 'NanoTrack v2': ('NanoTrack v2', 'fp32')}
    tables = re.findall(r'\| backend \| precision \| default model, 256 px .*?\n((?:\|.*\n)+)', text)
    kinds = [k for k in DATA['speed'] if k != 'about']
    assert len(tables) == len(kinds)
    for kind, table in zip(kinds, tables):
        rows = {}
        for line in table.splitlines()[1:]:
            cells = [c.strip() for c in line.strip('|').split('|')]
            rows[(cells[0].split(' (')[0], cells[1])] = float(re.sub(r'[*]', '', cells[2]).split(' ')[0])
        assert {c: rows[names[c]] for c in DATA['speed'][kind]} == DATA['speed'][kind], kind


def test_the_shipped_model_table_holds_the_cards_figures() -> None:
    (block,) = _figure_blocks('shipped_models')
    card = ' '.join((ROOT / 'docs' / 'models' / 'siamtpn_default.md').read_text().split())
    for figure in re.findall(r'\d+\.\d{3}|\b\d{3} \(', block.splitlines()[2]):
        assert figure.rstrip(' (') in card, figure


def test_the_script_writes_every_picture_the_docs_show(tmp_path: pathlib.Path) -> None:
    shown = {pathlib.Path(t).name for page in PAGES for t in links(page) if t.endswith('.png')
             and 'figures/' in t}
    subprocess.run([sys.executable, str(ROOT / 'scripts' / 'make_doc_figures.py'), '--out', str(tmp_path)],
                   check=True, capture_output=True, timeout=300)
    written = {p.name for p in tmp_path.glob('*.png')}
    committed = {p.name for p in FIGURES.glob('*.png')}
    assert shown <= written == committed, (shown, written, committed)
    # matplotlib is pinned (requirements/base.txt) and its fonts ship with it: the same data, the same bytes.
    stale = [name for name in sorted(written)
             if (tmp_path / name).read_bytes() != (FIGURES / name).read_bytes()]
    assert not stale, f'{stale} in docs/figures: not what the script draws; run scripts/make_doc_figures.py'
