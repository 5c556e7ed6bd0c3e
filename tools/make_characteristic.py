"""Write the default synthetic characteristic to config/characteristics/synthetic_kaplan.npz."""

from pathlib import Path

from kaplan_fcr_ros.model.synthetic import synthetic_kaplan

if __name__ == '__main__':
    out = Path(__file__).resolve().parent.parent / 'config' / 'characteristics'
    out.mkdir(parents=True, exist_ok=True)
    synthetic_kaplan().save_npz(out / 'synthetic_kaplan.npz')
    print(out / 'synthetic_kaplan.npz')
