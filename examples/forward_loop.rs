use ::cfra::model::{cfra as net, Config, Input, Variant};
use candle_core::{Device, Tensor};
fn main() {
    let (net, _) =
        net::build(&Config::paper(), Variant::Full, Input::Rgb, 0, &Device::Cpu).unwrap();
    let b: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(1);
    let train = std::env::args().nth(2).is_some();
    let x = Tensor::randn(0f32, 1., (b, 3, 224, 224), &Device::Cpu).unwrap();
    for _ in 0..20 {
        let y = net.forward_t(&x, train).unwrap();
        if train {
            y.sqr().unwrap().mean_all().unwrap().backward().unwrap();
        }
    }
}
