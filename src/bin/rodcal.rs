fn main() {
    println!("rodcal {}", rodcal::VERSION);
}
