use qmp_sim::{FetchEnv, Task, expert::Expert};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let task: Task = args[1].parse().unwrap();
    let n: u64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(20);
    let verbose = args.len() > 3 && args[3] == "v";
    let mut env = FetchEnv::new(task);
    let ex = Expert::new(task);
    let mut ok = 0;
    let t0 = std::time::Instant::now();
    let mut steps = 0;
    for s in 0..n {
        let mut o = env.reset(s);
        let mut last = None;
        for _ in 0..task.spec().episode_len {
            let a = ex.act(&o);
            let st = env.step(&a).unwrap();
            steps += 1;
            if verbose && s == std::env::var("SEED").ok().and_then(|x| x.parse().ok()).unwrap_or(0) {
                let ob = &st.obs.observation;
                println!("a={:?} grip={:.3?} blk={:.3?} fing={:.3?} fv={:.4?} goal={:.3?}", a.map(|x| (x*100.0).round()/100.0), &ob[0..3], ob.get(3..6), ob.get(9..11), ob.get(23..25), st.obs.desired_goal);
            }
            if verbose && std::env::var("CONTACTS").is_ok() { println!("   {:?}", env.debug_contacts()); }
            o = st.obs.clone();
            last = Some(st);
        }
        let st = last.unwrap();
        if st.is_success { ok += 1 } else if !verbose { println!("fail seed {s}: ach {:.3?} goal {:.3?}", st.obs.achieved_goal, st.obs.desired_goal); }
    }
    println!("{task}: {ok}/{n}  {:.0} steps/s", steps as f64 / t0.elapsed().as_secs_f64());
}
