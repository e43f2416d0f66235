use quell_validate::scenario::Scenario;
use std::path::Path;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let s = Scenario::load(Path::new(&args[1])).unwrap();
    let fmus = s.import(Path::new("target/fmus")).unwrap();
    for case in s
        .cases
        .iter()
        .filter(|c| args.get(2).is_none_or(|n| *n == c.name))
    {
        let t = std::time::Instant::now();
        let r = quell_validate::reference::reference_metrics(&s, case, &fmus).unwrap();
        for (k, m) in &r {
            println!(
                "{} {k} {:.2}s iae {:.9} ise {:.9}",
                case.name,
                t.elapsed().as_secs_f64(),
                m.iae,
                m.ise
            );
        }
    }
}
